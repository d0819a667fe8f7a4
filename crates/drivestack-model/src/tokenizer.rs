//! The text tokenizer: a Hugging Face `tokenizer.json` read through the `tokenizers` crate, and the Qwen3-VL chat
//! prompt with one image (spec §3).

use std::path::Path;

use crate::error::{ModelError, Result};

/// A loaded `tokenizer.json`.
pub struct TextTokenizer {
    inner: tokenizers::Tokenizer,
}

impl std::fmt::Debug for TextTokenizer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "TextTokenizer(vocab {})", self.inner.get_vocab_size(true))
    }
}

impl TextTokenizer {
    /// Reads `tokenizer.json`.
    pub fn from_file(path: &Path) -> Result<Self> {
        let inner = tokenizers::Tokenizer::from_file(path)
            .map_err(|e| ModelError::Tokenizer(format!("{}: {e}", path.display())))?;
        Ok(TextTokenizer { inner })
    }

    /// Parses the JSON text of a `tokenizer.json`.
    pub fn from_json_bytes(bytes: &[u8]) -> Result<Self> {
        let inner = tokenizers::Tokenizer::from_bytes(bytes).map_err(|e| ModelError::Tokenizer(e.to_string()))?;
        Ok(TextTokenizer { inner })
    }

    /// Token ids of `text` (special-token markers such as `<|im_start|>` are recognised; nothing is added).
    pub fn encode(&self, text: &str) -> Result<Vec<u32>> {
        let enc = self.inner.encode(text, false).map_err(|e| ModelError::Tokenizer(e.to_string()))?;
        Ok(enc.get_ids().to_vec())
    }

    /// Text of `ids`; special tokens are dropped when `skip_special`.
    pub fn decode(&self, ids: &[u32], skip_special: bool) -> Result<String> {
        self.inner.decode(ids, skip_special).map_err(|e| ModelError::Tokenizer(e.to_string()))
    }

    /// Size of the vocabulary, added tokens included.
    pub fn vocab_size(&self) -> usize {
        self.inner.get_vocab_size(true)
    }

    /// The `tokenizer.json` text of this tokenizer.
    pub fn to_json(&self) -> Result<String> {
        self.inner.to_string(false).map_err(|e| ModelError::Tokenizer(e.to_string()))
    }

    /// A copy with `tokens` appended as special tokens (ids from the current vocabulary size on, in order);
    /// tokens already present keep their ids.
    pub fn with_added_tokens(&self, tokens: &[String]) -> TextTokenizer {
        let mut inner = self.inner.clone();
        let added: Vec<tokenizers::AddedToken> =
            tokens.iter().map(|t| tokenizers::AddedToken::from(t.clone(), true)).collect();
        inner.add_special_tokens(&added);
        TextTokenizer { inner }
    }

    /// The id of a token string, if it is in the vocabulary.
    pub fn token_id(&self, token: &str) -> Option<u32> {
        self.inner.token_to_id(token)
    }
}

/// The chat-template prompt of one user turn with `image_tokens` image placeholders (0 = no image) before the
/// text, ending with the assistant header.
pub fn chat_prompt(text: &str, image_tokens: usize) -> String {
    let mut s = String::from("<|im_start|>user\n");
    if image_tokens > 0 {
        s.push_str("<|vision_start|>");
        for _ in 0..image_tokens {
            s.push_str("<|image_pad|>");
        }
        s.push_str("<|vision_end|>");
    }
    s.push_str(text);
    s.push_str("<|im_end|>\n<|im_start|>assistant\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A word-level tokenizer.json with the Qwen special tokens as added tokens.
    const TOKENIZER_JSON: &str = r#"{
      "version": "1.0",
      "truncation": null,
      "padding": null,
      "added_tokens": [
        {"id": 5, "content": "<|im_start|>", "single_word": false, "lstrip": false, "rstrip": false, "normalized": false, "special": true},
        {"id": 6, "content": "<|im_end|>", "single_word": false, "lstrip": false, "rstrip": false, "normalized": false, "special": true},
        {"id": 7, "content": "<|vision_start|>", "single_word": false, "lstrip": false, "rstrip": false, "normalized": false, "special": true},
        {"id": 8, "content": "<|vision_end|>", "single_word": false, "lstrip": false, "rstrip": false, "normalized": false, "special": true},
        {"id": 9, "content": "<|image_pad|>", "single_word": false, "lstrip": false, "rstrip": false, "normalized": false, "special": true}
      ],
      "normalizer": null,
      "pre_tokenizer": {"type": "Whitespace"},
      "post_processor": null,
      "decoder": null,
      "model": {"type": "WordLevel", "vocab": {"[UNK]": 0, "user": 1, "assistant": 2, "describe": 3, "it": 4}, "unk_token": "[UNK]"}
    }"#;

    #[test]
    fn encodes_the_chat_prompt_with_special_tokens() {
        let t = TextTokenizer::from_json_bytes(TOKENIZER_JSON.as_bytes()).expect("tokenizer");
        let ids = t.encode(&chat_prompt("describe it", 3)).expect("encode");
        assert_eq!(ids, vec![5, 1, 7, 9, 9, 9, 8, 3, 4, 6, 5, 2]);
        assert_eq!(t.token_id("<|image_pad|>"), Some(9));
        assert_eq!(t.decode(&[3, 4], true).expect("decode"), "describe it");
        assert!(TextTokenizer::from_json_bytes(b"{").is_err());
    }
}
